"""An entangled polyethylene-like melt: g1(t), D(M), tau_d(M), G(t), G', G'' and eta_0(M) with slip-springs.

The scene ``scenes.entangled_polyethylene`` (Table 1 HDPE at 450 K, Nm = 32,
polyethylene's b, ``SlipSprings()`` with its defaults), NVT at the EoS density,
one run per chain length Nb, on OpenMM's CPU platform with the numba backend
and one thread, at 0.1 dt_crit of the model with slip-springs. Each run gives

- g1(t), the middle bead's mean-square displacement, and its local slope
  d ln g1 / d ln t, against the Rouse chain's (analysis.rouse.monomer_msd of
  the middle bead);
- g3(t) and D_cm from its slope over the last half of the lags used, against
  Rouse's kT/(Nb zeta);
- the end-to-end vector's autocorrelation and tau_d, its integral (Rouse:
  (pi^2/12) tau_1 for a long chain; exact mode sum in the output);
- G(t) from ``StressReporter`` (every term's virial) through
  ``stress_relaxation``, with G', G'' and eta_0, against Rouse's
  (n_chains kT/V) sum_p exp(-2t/tau_p).

Each chain length's results are written to ``--out/Nb<N>.json`` as soon as its
run ends, so a killed campaign keeps what it finished (rerun with the same
options to do the rest). Within a run, every ``--save-every`` frames the
Simulation's checkpoint (slip-springs included), the stored frames and the
stress correlators go to ``--out/Nb<N>.partial/``: the same command resumes a
killed run from there, and ends with the results of an unkilled one. Then
results.md, gt.png, g1.png and d_of_m.png::

    NUMBA_NUM_THREADS=1 python examples/entangled_melt.py --out docs/rheology/entangled
    python examples/entangled_melt.py --quick --out entangled_quick   # a smoke run of seconds
"""

from __future__ import annotations

import json
import math
import os
import pickle
import shutil
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import openmm.unit as unit  # noqa: E402

from openmm_kernelbd import KernelBDModel, StabilityGuard, StressReporter, analysis, critical_timestep, run, stress_relaxation  # noqa: E402
from openmm_kernelbd.analysis import rouse  # noqa: E402
from openmm_kernelbd.analysis.statistics import Estimate  # noqa: E402
from openmm_kernelbd.forces.slip_springs import HOP_RULES, live_springs  # noqa: E402
from openmm_kernelbd.provenance import describe_machine  # noqa: E402
from openmm_kernelbd.running.checkpoint import load_checkpoint, save_checkpoint  # noqa: E402
from openmm_kernelbd.scenes import entangled_polyethylene  # noqa: E402
from openmm_kernelbd.scripting import script_parser  # noqa: E402

#: Groups of chains for the errors of g1, g3, D_cm and the end-to-end correlation.
GROUPS = 8
#: Blocks of the stress series for the errors of G(t).
STRESS_BLOCKS = 8
#: kJ/mol/nm^3 -> MPa.
MPA = 1.6605
#: The plateau window starts this many entanglement times tau_e past 0 and ends at this fraction of tau_d.
PLATEAU_START_TAU_E, PLATEAU_END_TAU_D = 3.0, 1.0 / 3.0

#: Polyethylene melt data to compare with. "read": from the abstract as found by this project's
#: literature search; "recalled": from memory, not read from a source at hand: check before quoting.
EXPERIMENT = {
    "G_N0_MPa": (2.6, "Fetters, Lohse, Richter, Witten, Zirkel, Macromolecules 27, 4639 (1994), PE at 413 K", "recalled"),
    "M_e": (828.0, "Fetters et al. 1994, as above (M_e = 4 rho R T / (5 G_N^0))", "recalled"),
    "D_exponent": (-2.4, "Tao, Lodge, von Meerwall, Macromolecules 33, 1747 (2000), hydrogenated polybutadiene, M/M_e >= 3 "
                         "(+-0.1; -2.28 +- 0.05 over seven polymers)", "read"),
    "eta_exponent": (3.4, "Tao, Lodge, von Meerwall 2000, as above (+-0.1)", "read"),
    "D_exponent_pearson": (-2.0, "Pearson, Ver Strate, von Meerwall, Schilling, Macromolecules 20, 1133 (1987), PE near 448 K",
                           "recalled"),
    "eta_exponent_pearson": (3.6, "Pearson et al. 1987, as above", "recalled"),
}


def parse(argv=None):
    parser = script_parser(__doc__, out="docs/rheology/entangled", quick="a smoke run of seconds")
    parser.add_argument("--chain-lengths", type=int, nargs="+", default=[5, 10, 20, 40])
    parser.add_argument("--beads", type=int, default=2400, help="beads per system (box at least the chains' R_ee)")
    parser.add_argument("--tau1", type=float, default=6.0, help="run length in Rouse times tau_1 of each chain length")
    parser.add_argument("--min-steps", type=int, default=40000, help="shortest run, steps (short chains)")
    parser.add_argument("--equilibration-tau1", type=float, default=0.5, help="time run and discarded first")
    parser.add_argument("--frames", type=int, default=50, help="steps between stored frames")
    parser.add_argument("--stress-interval", type=int, default=50, help="steps between stress samples")
    parser.add_argument("--timestep-fraction", type=float, default=0.1, help="dt / dt_crit")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--entanglement-mass", type=float, help="SlipSprings(entanglement_mass=...) in g/mol (default: polyethylene's)")
    parser.add_argument("--hop-barrier", type=float, default=0.0,
                        help="A_0 in kT: hop_rate = exp(-A_0) kT/(zeta b^2) (default 0, the authors' choice)")
    parser.add_argument("--hop-rule", choices=HOP_RULES, default="authors",
                        help="SlipSprings(hop_rule=...): the authors' q e^F (default) or Metropolis")
    parser.add_argument("--no-slip-springs", action="store_true", help="the same melt and time step without slip-springs")
    parser.add_argument("--save-every", type=int, default=100, help="frames between the saves a killed run resumes from")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--report-only", action="store_true", help="write the summary from the OUT/Nb*.json of the chain lengths, run nothing")
    args = parser.parse_args(argv)
    args.command = "python examples/entangled_melt.py " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.quick:
        args.chain_lengths, args.beads, args.tau1, args.min_steps = [5, 10], 200, 0.5, 400
        args.equilibration_tau1, args.frames, args.stress_interval = 0.05, 10, 10
    return args


def log_slope(t, g, g_err, points_per_decade=4):
    """d ln g / d ln t on logarithmically spaced lags (central differences) and its error, ignoring lag correlations."""
    t, g, g_err = (np.asarray(a, dtype=float) for a in (t, g, g_err))
    keep = t > 0
    t, g, g_err = t[keep], g[keep], g_err[keep]
    edges = np.unique(np.round(np.geomspace(1, len(t), int(points_per_decade * math.log10(len(t))) + 2)).astype(int) - 1)
    tt, gg, ee = t[edges], g[edges], g_err[edges]
    mid = np.sqrt(tt[1:] * tt[:-1])
    dlog = np.log(tt[1:] / tt[:-1])
    slope = np.log(gg[1:] / gg[:-1]) / dlog
    error = np.hypot(ee[1:] / gg[1:], ee[:-1] / gg[:-1]) / dlog
    return mid, slope, error


def grouped(curves):
    """Mean and standard error over groups (axis 0)."""
    curves = np.asarray(curves)
    return curves.mean(axis=0), curves.std(axis=0, ddof=1) / math.sqrt(len(curves))


def end_to_end_correlation(ree, max_lag):
    """<R(t).R(0)> / <R^2> per chain group: ``ree`` (frames, chains, 3)."""
    n = ree.shape[0]
    c = np.array([np.mean(np.sum(ree[m:] * ree[: n - m], axis=2), axis=0) for m in range(max_lag)])  # (lags, chains)
    return c / np.mean(np.sum(ree**2, axis=2), axis=0)


def _save_partial(folder, key, simulation, frames, correlators, cpu_s):
    """Write the run so far to ``folder`` whole or not at all: built beside it, then swapped in by renames."""
    fresh, old = folder.with_name(folder.name + ".new"), folder.with_name(folder.name + ".old")
    shutil.rmtree(fresh, ignore_errors=True)
    fresh.mkdir(parents=True)
    save_checkpoint(simulation, fresh / "state.chk")
    np.savez(fresh / "frames.npz", **{name: np.array(values) for name, values in frames.items()})
    (fresh / "correlators.pkl").write_bytes(pickle.dumps(correlators))
    (fresh / "progress.json").write_text(json.dumps({"key": key, "frames": len(frames["middle"]), "cpu_s": cpu_s}))
    if folder.exists():
        folder.rename(old)
    fresh.rename(folder)
    shutil.rmtree(old, ignore_errors=True)


def _load_partial(folder, key, simulation):
    """(frames, correlators, cpu_s) of a saved run with this key, loaded into ``simulation``; None if there is none."""
    old = folder.with_name(folder.name + ".old")
    if not folder.exists() and old.exists():  # killed between the two renames: the previous save is whole
        old.rename(folder)
    progress = folder / "progress.json"
    record = json.loads(progress.read_text()) if progress.exists() else None
    if record is None or record["key"] != key:
        return None
    load_checkpoint(simulation, folder / "state.chk")
    with np.load(folder / "frames.npz") as stored:
        frames = {name: list(stored[name]) for name in stored.files}
    if len(frames["middle"]) != record["frames"]:
        raise RuntimeError(f"{folder}: frames.npz holds {len(frames['middle'])} frames, progress.json {record['frames']}")
    return frames, pickle.loads((folder / "correlators.pkl").read_bytes()), record["cpu_s"]


def simulate(scene, nb, args, key=None):
    """One NVT run of ``args.beads // nb`` chains of ``nb``; returns the stored frames and the stress correlators.

    With ``key`` (the run's options), saves to ``--out/Nb<nb>.partial`` every
    ``args.save_every`` frames and resumes from there when the key matches.
    """
    b, probe = scene.bond_length, scene.dynamics
    # without slip-springs: the same melt at the same time step (that of the model with them), for the comparison
    model = KernelBDModel(scene.melt.fluid, n_neighbors=scene.model.n_neighbors) if args.no_slip_springs else scene.model
    dynamics = type(probe)(timestep=args.timestep_fraction * critical_timestep(scene.model, probe, bond_length=b),
                           friction=probe.friction)
    chains = max(2, args.beads // nb)
    n = chains * nb
    kT, zeta, b_nm = model.fluid.kT, dynamics.zeta, b.value_in_unit(unit.nanometer)
    tau1 = float(rouse.relaxation_time(1, nb, b_nm, zeta, kT))
    steps = max(args.min_steps, int(args.tau1 * tau1 / dynamics.dt))
    steps = int(math.ceil(steps / args.frames / args.stress_interval)) * args.frames * args.stress_interval
    equilibration = int(math.ceil(args.equilibration_tau1 * tau1 / dynamics.dt / args.frames)) * args.frames
    simulation = model.create_simulation(n, dynamics, seed=args.seed + nb, backend="numba", platform="CPU",
                                         platform_properties={"Threads": "1"}, chain_length=nb, bond_length=b)
    guard = StabilityGuard(model, dynamics, bond_length=b)
    print(f"Nb = {nb}: {chains} chains, dt = {dynamics.dt:.4g} ps, tau_1 = {tau1 / 1e3:.4g} ns, "
          f"{equilibration} + {steps} steps", flush=True)
    stress = StressReporter(None, args.stress_interval, block_samples=max(16, steps // args.stress_interval // STRESS_BLOCKS))
    frames = {"middle": [], "ends": [], "com": [], "springs": []}
    partial = args.out / f"Nb{nb}.partial"
    cpu0, cpu_before = time.process_time(), 0.0
    resumed = _load_partial(partial, key, simulation) if key is not None else None
    if resumed is None:
        run(simulation, equilibration, guard, progress=False)
    else:
        frames, stress.correlators, cpu_before = resumed
        print(f"  Nb = {nb}: resumed from {partial} at frame {len(frames['middle'])}", flush=True)
    simulation.reporters.append(stress)
    report_every = max(1, steps // args.frames // 10)
    for k in range(len(frames["middle"]), steps // args.frames):
        run(simulation, args.frames, guard, progress=False)
        x = simulation.context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)
        x = x.reshape(chains, nb, 3)
        frames["middle"].append(x[:, nb // 2])
        frames["ends"].append(x[:, -1] - x[:, 0])
        frames["com"].append(x.mean(axis=1))
        frames["springs"].append(0 if args.no_slip_springs else len(live_springs(simulation).pairs))
        if not args.no_progress and (k + 1) % report_every == 0:
            print(f"  Nb = {nb}: {(k + 1) * args.frames}/{steps} steps", flush=True)
        if key is not None and (k + 1) % args.save_every == 0 and k + 1 < steps // args.frames:
            _save_partial(partial, key, simulation, frames, stress.correlators, cpu_before + time.process_time() - cpu0)
    simulation.reporters.remove(stress)
    box = simulation.context.getState().getPeriodicBoxVectors(asNumpy=True).value_in_unit(unit.nanometer)
    volume = float(box[0][0] * box[1][1] * box[2][2])
    info = {"chains": chains, "n": n, "dt_ps": dynamics.dt, "zeta": zeta, "kT": kT, "b_nm": b_nm, "tau1_ps": tau1,
            "steps": steps, "equilibration_steps": equilibration, "volume_nm3": volume, "box_nm": float(box[0][0]),
            "kmc_counts": {} if args.no_slip_springs else live_springs(simulation).counts, "slip_springs": not args.no_slip_springs,
            "cpu_s_before_resume": cpu_before}
    return (info, *(np.array(frames[name]) for name in ("middle", "ends", "com", "springs")), stress.correlators)


def analyse(scene, nb, args, info, middle, ends, com, springs, correlators):
    chains, frame_ps = info["chains"], args.frames * info["dt_ps"]
    kT, zeta, b = info["kT"], info["zeta"], info["b_nm"]
    groups = np.array_split(np.arange(chains), min(GROUPS, chains))
    n_lags = len(middle) // 2  # lags up to half the run: every lag has at least half the origins
    lags = np.arange(n_lags) * frame_ps
    g1 = grouped([analysis.mean_squared_displacement(middle[:, g], frame_ps)[1][:n_lags] for g in groups])
    g3 = grouped([analysis.mean_squared_displacement(com[:, g], frame_ps)[1][:n_lags] for g in groups])
    window = slice(n_lags // 2, n_lags)
    d_groups = [np.polyfit(lags[window], analysis.mean_squared_displacement(com[:, g], frame_ps)[1][window], 1)[0] / 6
                for g in groups]
    d_cm = Estimate(float(np.mean(d_groups)), float(np.std(d_groups, ddof=1) / math.sqrt(len(groups))))
    cee = end_to_end_correlation(ends, n_lags)
    cee_mean, cee_err = grouped([cee[:, g].mean(axis=1) for g in groups])
    # tau_d = integral of the correlation up to its first fall below 0.05 (the noisy tail adds only error)
    below = np.nonzero(cee_mean < 0.05)[0]
    cut = below[0] if len(below) else n_lags
    tau_groups = [np.trapezoid(cee[:cut, g].mean(axis=1), lags[:cut]) for g in groups]
    tau_d = Estimate(float(np.mean(tau_groups)), float(np.std(tau_groups, ddof=1) / math.sqrt(len(groups))))
    rouse_tau_d = float(np.trapezoid(rouse.end_to_end_correlation(lags[:cut], nb, b, zeta, kT), lags[:cut]))
    reached = bool(len(below))
    g_t = stress_relaxation(correlators, args.stress_interval * info["dt_ps"] * unit.picosecond,
                            info["volume_nm3"] * unit.nanometer**3, scene.model.fluid.temperature,
                            blocks=STRESS_BLOCKS)
    t_max = (lags[cut - 1] if reached else lags[-1]) * unit.picosecond
    eta = g_t.viscosity(t_max=t_max)
    p = np.arange(1, nb)
    tau_p = rouse.relaxation_time(p, nb, b, zeta, kT)
    rouse_eta = chains * kT / info["volume_nm3"] * float(np.sum(tau_p / 2))
    omega = np.geomspace(0.3 / t_max.value_in_unit(unit.picosecond), 1.0 / (args.stress_interval * info["dt_ps"]), 16)
    storage, loss, storage_err, loss_err = g_t.storage_loss(omega / unit.picosecond, t_max=t_max)
    middle_rouse = rouse.bead_msd(lags, nb // 2 + 1, nb, b, zeta, kT)  # the stored bead, index nb // 2
    return {
        "chain_length": nb, "molar_mass": nb * scene.model.fluid.mass, **info, "frame_ps": frame_ps,
        "springs_per_chain": analysis.block_average(springs / chains) if springs.any() else Estimate(0.0, 0.0),
        "target_springs_per_chain": 0.5 * nb * scene.model.fluid.mass / scene.slip_springs.entanglement_mass,
        "lags_ps": lags, "g1": g1, "g1_rouse": middle_rouse, "g3": g3,
        "d_cm_nm2_ps": d_cm, "d_rouse_nm2_ps": rouse.center_of_mass_diffusion(nb, zeta, kT),
        "ree_corr": (cee_mean, cee_err), "ree_corr_rouse": rouse.end_to_end_correlation(lags, nb, b, zeta, kT),
        "tau_d_ps": tau_d, "tau_d_rouse_ps": rouse_tau_d, "tau_d_reached": reached,
        "g_times_ps": g_t.times, "G": g_t.G, "G_error": g_t.G_error,
        "G_rouse": chains * kT / info["volume_nm3"] * np.sum(np.exp(-2 * g_t.times[:, None] / tau_p), axis=1),
        "viscosity_kj_mol_nm3_ps": eta, "rouse_viscosity_kj_mol_nm3_ps": rouse_eta, "t_max_ps": t_max.value_in_unit(unit.picosecond),
        "omega_per_ps": omega, "storage": storage, "loss": loss, "storage_error": storage_err, "loss_error": loss_err,
    }


def power_law_fit(m, y, y_err):
    """Exponent and its error of y ~ m^a by weighted least squares in logs."""
    x, ly, w = np.log(m), np.log(y), (np.asarray(y) / np.asarray(y_err)) ** 2
    a = np.vstack([x, np.ones_like(x)]).T
    cov = np.linalg.inv(a.T @ (a * w[:, None]))
    coef = cov @ (a.T @ (w * ly))
    return Estimate(float(coef[0]), float(math.sqrt(cov[0, 0])))


def _plain(value):
    if isinstance(value, Estimate):
        return [value.value, value.error]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def build_scene(args):
    """The entangled polyethylene scene with the options' slip-springs (``--entanglement-mass``, ``--hop-barrier``, ``--hop-rule``)."""
    options = {} if args.entanglement_mass is None else {"entanglement_mass": args.entanglement_mass * unit.dalton}
    if args.hop_rule != "authors":
        options["hop_rule"] = args.hop_rule
    scene = entangled_polyethylene(**options)
    if args.hop_barrier:
        # slower hops, by a barrier A_0 above the baseline (theory-slip-springs.md section 5)
        b = scene.bond_length.value_in_unit(unit.nanometer)
        nu = math.exp(-args.hop_barrier) * scene.model.fluid.kT / (scene.dynamics.zeta * b**2)
        scene = entangled_polyethylene(**options, hop_rate=nu / unit.picosecond)
    return scene


def main(argv=None):
    args = parse(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    scene = build_scene(args)
    results = []
    for nb in args.chain_lengths:
        path = args.out / f"Nb{nb}.json"
        key = {"command_options": args.command.split(" ", 2)[-1], "chain_length": nb}
        if args.report_only:
            results.append(json.loads(path.read_text()))
            continue
        if path.exists() and json.loads(path.read_text()).get("key") == key:
            print(f"Nb = {nb}: done earlier, read from {path}")
            results.append(json.loads(path.read_text()))
            continue
        cpu0, wall0 = time.process_time(), time.perf_counter()
        r = analyse(scene, nb, args, *simulate(scene, nb, args, key))
        r.update(key=key, cpu_s=r["cpu_s_before_resume"] + time.process_time() - cpu0, wall_s=time.perf_counter() - wall0,
                 load_average=os.getloadavg()[0], machine=describe_machine(), command=args.command)
        path.write_text(json.dumps({k: _plain(v) for k, v in r.items()}, default=_plain))
        shutil.rmtree(args.out / f"Nb{nb}.partial", ignore_errors=True)  # the results hold it all now
        results.append(json.loads(path.read_text()))
        print(f"Nb = {nb}: D_cm/D_Rouse = {r['d_cm_nm2_ps'].value / r['d_rouse_nm2_ps']:.3f}, "
              f"tau_d/tau_d,Rouse = {r['tau_d_ps'].value / r['tau_d_rouse_ps']:.3f} ({r['cpu_s']:.0f} CPU s)", flush=True)
    summary = summarise(scene, results)
    (args.out / "results.json").write_text(json.dumps(summary, indent=1, default=_plain))
    plot(args.out, results)
    write_markdown(args.out / "results.md", args, results, summary, scene)
    print((args.out / "results.md").read_text())
    return summary


def entanglement_time(scene, r) -> float:
    """tau_e [ps]: the Rouse time of one entanglement strand, zeta b^2 N_e^2 / (3 pi^2 kT), N_e = M_e/m beads."""
    n_e = scene.slip_springs.entanglement_mass / scene.model.fluid.mass
    return r["zeta"] * r["b_nm"] ** 2 * n_e**2 / (3 * math.pi**2 * r["kT"])


#: D_cm enters the fitted D(M) only where g3 is diffusive over D's lags: its slope there at least this.
#: (The runs in docs/rheology/entangled gave 0.92-1.04 with the defaults and 0.47-0.85 with a barrier or denser
#: springs: any threshold above 0.85 and up to 0.92 splits them alike.)
DIFFUSIVE_G3_SLOPE = 0.9


def g3_fit_slope(r) -> float:
    """ln(g3(t2)/g3(t1))/ln(t2/t1) over the last half of the lags, where D_cm is fitted (1 where diffusive)."""
    lags, g3 = np.array(r["lags_ps"]), np.array(r["g3"][0])
    first = len(lags) // 2
    return float(np.log(g3[-1] / g3[first]) / np.log(lags[-1] / lags[first]))


def plateau(scene, r):
    """G(t) [MPa] averaged over 3 tau_e <= t <= tau_d/3, and Rouse's over the same lags; None if the window is empty.

    The error is the mean of the lags' errors (lags treated as fully correlated: an upper bound).
    """
    t = np.array(r["g_times_ps"])
    window = (t >= PLATEAU_START_TAU_E * entanglement_time(scene, r)) & (t <= PLATEAU_END_TAU_D * r["tau_d_ps"][0])
    if window.sum() < 2:
        return None
    return {**window_statistics(r, window), "network": phantom_network_modulus(r)}


def window_statistics(r, window):
    """G [MPa] over the lags ``window`` (a mask of r's G(t) lags): its mean, its halves' slope, and Rouse's.

    Errors: each mean's is the mean of its lags' errors (an upper bound). Flatness: the slope
    ln(G_2/G_1)/ln(t_2/t_1) between the window's halves, t_k their geometric mean lags (a plateau: 0);
    None where a half's mean is not positive.
    """
    t = np.array(r["g_times_ps"])[window]
    g, e, rouse_g = (np.array(r[k])[window] * MPA for k in ("G", "G_error", "G_rouse"))
    half = len(g) // 2
    first, second = slice(0, half), slice(half, len(g))
    span = float(np.mean(np.log(t[second])) - np.mean(np.log(t[first])))
    slope = None
    if g[first].mean() > 0 and g[second].mean() > 0:
        slope = Estimate(float(np.log(g[second].mean() / g[first].mean()) / span),
                         float(math.hypot(e[first].mean() / g[first].mean(), e[second].mean() / g[second].mean()) / span))
    return {"G": Estimate(float(g.mean()), float(e.mean())), "G_rouse": float(rouse_g.mean()),
            "G_halves": [Estimate(float(g[k].mean()), float(e[k].mean())) for k in (first, second)],
            "from_ns": float(t[0] / 1e3), "to_ns": float(t[-1] / 1e3), "lags": int(len(t)),
            "slope": slope, "rouse_slope": float(np.log(rouse_g[second].mean() / rouse_g[first].mean()) / span)}


def phantom_network_modulus(r):
    """xi kT/V [MPa] with its error: the modulus the springs would give if they neither slid nor were renewed.

    Held fixed, the springs make the melt a phantom network of Gaussian springs (the EoS adds no
    equilibrium shear stress), whose modulus is xi kT/V with xi its cycle rank (Flory 1976; any
    functionality and strand lengths). With beads as vertices and bonds and springs as edges,
    xi = E - V + C = M - n_chains + C; C = 1, since a chain without a spring end has probability
    exp(-2 M/n_chains). None without springs.
    """
    springs, springs_err = r.get("springs_per_chain", (0.0, 0.0))
    if springs <= 0:
        return None
    scale = r["kT"] / r["volume_nm3"] * MPA
    return Estimate(float((r["chains"] * (springs - 1) + 1) * scale), float(r["chains"] * springs_err * scale))


def spring_renewal(r):
    """The springs' traffic against their reptation along the chains (docs/theory-slip-springs.md section 5, eq. 9).

    h: hops per spring per step; tau_s = 4 N^2/(pi^2 h) steps, the time on which a spring end diffusing along
    its chain with D_s = h/4 beads^2 per step forgets where it was; the mean lifetime is the springs' number over
    their destruction rate (short-lived springs born near chain ends weigh in it, so it grows as N, not N^2),
    None if no spring was destroyed in the run. None without springs or hops.
    """
    springs = r.get("springs_per_chain", (0.0, 0.0))[0] * r["chains"]
    counts = r.get("kmc_counts")
    if springs <= 0 or not counts or counts["hops"] == 0:
        return None
    h = counts["hops"] / (springs * r["steps"])
    tau_s_ps = 4.0 * r["chain_length"] ** 2 / (math.pi**2 * h) * r["dt_ps"]
    lifetime_ps = springs * r["steps"] / counts["destroyed"] * r["dt_ps"] if counts["destroyed"] else None
    return {"hops_per_spring_step": h, "tau_s_ps": tau_s_ps, "tau_s_over_tau1": tau_s_ps / r["tau1_ps"],
            "tau_d_over_tau_s": r["tau_d_ps"][0] / tau_s_ps, "mean_lifetime_ps": lifetime_ps,
            "destroyed": counts["destroyed"]}


#: The window of g1's reptation regime, fixed before looking: from this many tau_e to this fraction of tau_1.
G1_WINDOW_TAU_E, G1_WINDOW_TAU_1 = 10.0, 1.0 / 3.0


def g1_window_slope(scene, r):
    """g1's mean slope ln(g1(t2)/g1(t1))/ln(t2/t1) over 10 tau_e <= t <= tau_1/3, and Rouse's; None if the window is empty.

    The error treats the two lags' errors as independent; they are positively correlated, so it is an upper bound.
    """
    t = np.array(r["lags_ps"])
    t1, t2 = G1_WINDOW_TAU_E * entanglement_time(scene, r), G1_WINDOW_TAU_1 * r["tau1_ps"]
    i, j = int(np.searchsorted(t, t1)), int(np.searchsorted(t, t2)) - 1
    if i < 1 or j <= i or t[j] < 2 * t[i]:
        return None
    g, e = (np.array(a) for a in r["g1"])
    rouse = np.array(r["g1_rouse"])
    dlog = math.log(t[j] / t[i])
    slope = math.log(g[j] / g[i]) / dlog
    return {"from_ns": float(t[i] / 1e3), "to_ns": float(t[j] / 1e3),
            "slope": [slope, math.hypot(e[j] / g[j], e[i] / g[i]) / dlog], "rouse_slope": math.log(rouse[j] / rouse[i]) / dlog}


def fitted(results, name) -> np.ndarray:
    """Which chain lengths enter the power-law fit of ``name`` ("D_cm", "tau_d" or "eta_0").

    tau_d and eta_0 are integrals cut where the run ended when the correlation had not decayed: lower bounds, not fitted;
    a D_cm from a g3 not yet diffusive is not the diffusion coefficient: not fitted either.
    """
    if name == "D_cm":
        return np.array([g3_fit_slope(r) >= DIFFUSIVE_G3_SLOPE for r in results], dtype=bool)
    return np.array([r["tau_d_reached"] for r in results], dtype=bool)


def summarise(scene, results):
    m = np.array([r["molar_mass"] for r in results])
    out = {"molar_mass": m.tolist(), "tau_e_ps": entanglement_time(scene, results[0]),
           "plateau": {str(r["chain_length"]): _plain(plateau(scene, r)) for r in results},
           "g1_window": {str(r["chain_length"]): g1_window_slope(scene, r) for r in results},
           "spring_renewal": {str(r["chain_length"]): spring_renewal(r) for r in results}}
    longest = plateau(scene, results[-1])
    if longest is not None:
        # M_e from the plateau, as Fetters et al. define it: G_N^0 = (4/5) rho R T / M_e
        rho_rt = scene.model.fluid.reference_density.value_in_unit(unit.kilogram / unit.meter**3) * 8.314462618 \
            * scene.model.fluid.temperature.value_in_unit(unit.kelvin)  # [Pa g/mol] with rho in kg/m^3 -> g/m^3 x 1e-3
        g = longest["G"]
        m_e = 0.8 * rho_rt * 1e3 / (g.value * 1e6)
        out["M_e_from_plateau"] = [m_e, m_e * g.error / g.value]
    out["decayed_chain_lengths"] = [r["chain_length"] for r, ok in zip(results, fitted(results, "tau_d")) if ok]
    out["diffusive_chain_lengths"] = [r["chain_length"] for r, ok in zip(results, fitted(results, "D_cm")) if ok]
    for name, key in (("D_cm", "d_cm_nm2_ps"), ("tau_d", "tau_d_ps"), ("eta_0", "viscosity_kj_mol_nm3_ps")):
        use = fitted(results, name)
        y = np.array([r[key][0] for r in results])[use]
        e = np.array([r[key][1] for r in results])[use]
        if len(y) >= 2 and np.all(y > 0) and np.all(e > 0):
            out[f"{name}_exponent_all"] = _plain(power_law_fit(m[use], y, e))
            if len(y) >= 3:
                out[f"{name}_exponent_longest3"] = _plain(power_law_fit(m[use][-3:], y[-3:], e[-3:]))
    return out


def plot(out, results):
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    for r in results:
        t = np.array(r["g_times_ps"]) / 1e3
        g, e = np.array(r["G"]) * MPA, np.array(r["G_error"]) * MPA
        line = ax[0].errorbar(t, g, yerr=e, fmt="o", ms=3, label=f"Nb = {r['chain_length']}")
        ax[0].plot(t, np.array(r["G_rouse"]) * MPA, "-", color=line[0].get_color(), lw=0.8)
        w = np.array(r["omega_per_ps"]) * 1e3
        ax[1].errorbar(w, np.array(r["storage"]) * MPA, yerr=np.array(r["storage_error"]) * MPA, fmt="o-", ms=3,
                       color=line[0].get_color(), label=f"G' Nb = {r['chain_length']}")
        ax[1].errorbar(w, np.array(r["loss"]) * MPA, yerr=np.array(r["loss_error"]) * MPA, fmt="s--", ms=3,
                       color=line[0].get_color(), label="G''")
    ax[0].set_ylim(0.05, None)  # lags whose G is inside its noise (error bars reaching below zero) are cut at the bottom
    ax[0].set(xscale="log", yscale="log", xlabel="t [ns]", ylabel="G(t) [MPa]", title="G(t); lines: Rouse, same chains")
    ax[1].set(xscale="log", yscale="log", xlabel=r"$\omega$ [1/ns]", ylabel="G', G'' [MPa]")
    ax[0].legend(fontsize=8)
    ax[1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "gt.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    for r in results:
        t = np.array(r["lags_ps"])
        g1, e1 = (np.array(a) for a in r["g1"])
        line = ax[0].plot(t[1:] / 1e3, g1[1:], label=f"Nb = {r['chain_length']}")[0]
        ax[0].plot(t[1:] / 1e3, np.array(r["g1_rouse"])[1:], ":", color=line.get_color())
        mid, s, se = log_slope(t, g1, e1)
        ax[1].errorbar(mid / 1e3, s, yerr=se, fmt="o-", ms=3, color=line.get_color(), label=f"Nb = {r['chain_length']}")
    for level, text in ((0.5, "Rouse 1/2"), (0.25, "reptation 1/4")):
        ax[1].axhline(level, color="grey", lw=0.6, ls="--")
        ax[1].text(0.02, level + 0.01, text, fontsize=7, transform=ax[1].get_yaxis_transform())
    ax[0].set(xscale="log", yscale="log", xlabel="t [ns]", ylabel="g1(t) [nm$^2$]", title="middle bead; dotted: Rouse")
    ax[1].set(xscale="log", xlabel="t [ns]", ylabel="d ln g1 / d ln t", ylim=(0, 1.1))
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "g1.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(1, 3, figsize=(13, 4))
    m = np.array([r["molar_mass"] for r in results])
    for k, (name, key, ref, label) in enumerate((("D_cm", "d_cm_nm2_ps", "d_rouse_nm2_ps", "D_cm [nm$^2$/ns]"),
                                                  ("tau_d", "tau_d_ps", "tau_d_rouse_ps", r"$\tau_d$ [ns]"),
                                                  ("eta_0", "viscosity_kj_mol_nm3_ps", "rouse_viscosity_kj_mol_nm3_ps", r"$\eta_0$ [Pa s]"))):
        scale = {0: 1e3, 1: 1e-3, 2: MPA * 1e-6}[k]  # nm^2/ps -> nm^2/ns; ps -> ns; kJ/mol/nm^3 ps -> Pa s
        y = np.array([r[key] for r in results])
        use = fitted(results, name)  # the points the fits leave out are drawn hollow
        ax[k].errorbar(m[use], y[use, 0] * scale, yerr=y[use, 1] * scale, fmt="o", color="C0", label="slip-springs")
        if not use.all():
            ax[k].errorbar(m[~use], y[~use, 0] * scale, yerr=y[~use, 1] * scale, fmt="o", mfc="none", color="C0",
                           label="not fitted (" + ("g3 not diffusive" if name == "D_cm" else "not decayed: a lower bound") + ")")
        ax[k].plot(m, np.array([r[ref] for r in results]) * scale, "--", color="C1", label="Rouse, same chains")
        ax[k].set(xscale="log", yscale="log", xlabel="M [g/mol]", ylabel=label)
        ax[k].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "d_of_m.png", dpi=120)
    plt.close(fig)


def machine_line(results) -> str:
    """The machine of the runs; where they ran on different machines, each with its chain lengths (CPU times differ)."""
    machines = {}
    for r in results:
        machines.setdefault(r["machine"], []).append(str(r["chain_length"]))
    if len(machines) == 1:
        return f"Machine: {results[0]['machine']}"
    return "Machines: " + "; ".join(f"{m} (Nb = {', '.join(nbs)})" for m, nbs in machines.items())


def write_markdown(path, args, results, summary, scene):
    r0 = results[0]
    lines = [
        "# An entangled polyethylene-like melt: dynamics and stress relaxation with slip-springs",
        "",
        "Commands (the runs; then the summary): " + "; ".join(
            f"`NUMBA_NUM_THREADS=1 {c}`" for c in dict.fromkeys([r["command"] for r in results] + [args.command])),
        machine_line(results) + "; load average at the end of each run: "
        + ", ".join(f"{r['load_average']:.1f}" for r in results) + ".",
        "CPU time per chain length: " + ", ".join(f"Nb = {r['chain_length']}: {r['cpu_s']:.0f} s" for r in results)
        + " (one thread).",
        f"Scene: `scenes.entangled_polyethylene()`; dt = {r0['dt_ps']:.4g} ps ({args.timestep_fraction} dt_crit), "
        f"NVT, one run per chain length, seed {args.seed} + Nb. Slip-springs: "
        f"{scene.slip_springs.describe() if r0.get('slip_springs', True) else 'none (--no-slip-springs; dt of the model with them)'}.",
        "",
        "| Nb | M [g/mol] | chains | box [nm] | springs/chain (target) | run [tau_1] | D_cm/D_Rouse | g3's slope (D's lags) | tau_d [ns] | tau_d/Rouse | eta_0 [Pa s] | eta_0/Rouse |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        s, d, td, eta = r["springs_per_chain"], r["d_cm_nm2_ps"], r["tau_d_ps"], r["viscosity_kj_mol_nm3_ps"]
        lines.append(
            f"| {r['chain_length']} | {r['molar_mass']:.0f} | {r['chains']} | {r['box_nm']:.3g} | {s[0]:.2f} +- {s[1]:.2f} "
            f"({r['target_springs_per_chain']:.2f}) | {r['steps'] * r['dt_ps'] / r['tau1_ps']:.2g} | "
            f"{d[0] / r['d_rouse_nm2_ps']:.3f} +- {d[1] / r['d_rouse_nm2_ps']:.3f} | {g3_fit_slope(r):.2f} | {td[0] / 1e3:.4g} +- {td[1] / 1e3:.2g}"
            f"{'' if r['tau_d_reached'] else ' (not decayed)'} | {td[0] / r['tau_d_rouse_ps']:.3f} +- {td[1] / r['tau_d_rouse_ps']:.3f} | "
            f"{eta[0] * 1.6605e-6:.3g} +- {eta[1] * 1.6605e-6:.2g} | {eta[0] / r['rouse_viscosity_kj_mol_nm3_ps']:.2f} +- "
            f"{eta[1] / r['rouse_viscosity_kj_mol_nm3_ps']:.2f} |")
    lines += ["", "Power laws, weighted least squares in logs (error from the fit). tau_d and eta_0 are fitted only over the chain "
              f"lengths whose end-to-end correlation fell below 0.05 within half the run ({summary['decayed_chain_lengths']}); "
              "elsewhere the integrals stop where the run did and are lower bounds. D_cm is the slope of g3 over the last half "
              f"of the lags used; where g3's log-slope over those lags (in the table) is below {DIFFUSIVE_G3_SLOPE:g}, g3 is "
              "still sub-diffusive there, so D_cm is not yet the diffusion coefficient and is not fitted: D_cm is fitted over "
              f"{summary['diffusive_chain_lengths']}.", ""]
    for name, theory in (("D_cm", "Rouse -1, reptation -2, transient network -1"),
                         ("tau_d", "Rouse 2, reptation 3-3.4, transient network 2"),
                         ("eta_0", "Rouse 1, reptation 3-3.4, transient network 2")):
        parts = [f"{label} {summary[key][0]:.2f} +- {summary[key][1]:.2f}" for key, label in
                 ((f"{name}_exponent_all", "all lengths"), (f"{name}_exponent_longest3", "longest three")) if key in summary]
        lines.append(f"- {name} ~ M^a: " + "; ".join(parts) + f" ({theory}).")
    renewal = [(r, summary["spring_renewal"].get(str(r["chain_length"]))) for r in results]
    if any(row is not None for _, row in renewal):
        lines += ["", "The transient network's exponents are the prediction of docs/theory-slip-springs.md section 5 for "
                  "tau_s >> tau_1 (below), where springs reptate along their chains at a rate that does not depend on N.",
                  "", "## The springs' renewal against their reptation along the chains (theory section 5, eq. 9)", "",
                  "h: hops per spring per step; tau_s = 4 N^2/(pi^2 h) dt, the time a spring end diffusing along its "
                  "chain with D_s = h/4 beads^2 per step takes to forget where it was; tau_s/tau_1 is predicted to be one "
                  "number for all chain lengths. Mean lifetime: the springs' number over their destruction rate (short-lived "
                  "springs born near chain ends weigh in it).", "",
                  "| Nb | h | tau_s [ns] | tau_s/tau_1 | tau_d/tau_s | mean lifetime [ns] | springs destroyed |",
                  "|---|---|---|---|---|---|---|"]
        for r, row in renewal:
            if row is not None:
                lines.append(f"| {r['chain_length']} | {row['hops_per_spring_step']:.3g} | {row['tau_s_ps'] / 1e3:.3g} | "
                             f"{row['tau_s_over_tau1']:.3g} | {row['tau_d_over_tau_s']:.3g}"
                             f"{'' if r['tau_d_reached'] else ' (tau_d a lower bound)'} | "
                             f"{'longer than the run' if row['mean_lifetime_ps'] is None else format(row['mean_lifetime_ps'] / 1e3, '.3g')} | "
                             f"{row['destroyed']} |")
    lines += ["", f"## g1 between {G1_WINDOW_TAU_E:g} tau_e and tau_1/{1 / G1_WINDOW_TAU_1:g} (the window fixed in advance)", "",
              "Mean slope d ln g1/d ln t over the window; error from the groups of chains, the two ends taken as independent "
              "(an upper bound). Doi-Edwards: 1/4 between tau_e and the Rouse time; Rouse: 1/2.", "",
              "| Nb | window [ns] | slope | (slope - 1/2)/error | Rouse's slope, same chains and window |", "|---|---|---|---|---|"]
    for r in results:
        g = summary["g1_window"][str(r["chain_length"])]
        if g is None:
            lines.append(f"| {r['chain_length']} | empty (tau_1/3 < 20 tau_e) | | | |")
            continue
        lines.append(f"| {r['chain_length']} | {g['from_ns']:.3g}-{g['to_ns']:.3g} | {g['slope'][0]:.3f} +- {g['slope'][1]:.3f} | "
                     f"{(g['slope'][0] - 0.5) / g['slope'][1]:.1f} | {g['rouse_slope']:.3f} |")
    lines += ["", f"## The plateau (tau_e = {summary['tau_e_ps'] / 1e3:.3g} ns: the Rouse time of one entanglement strand of "
              "M_e/m beads)", "",
              "G(t) averaged over 3 tau_e <= t <= tau_d/3 (error: the mean of the lags' errors, an upper bound), and the Rouse "
              "G(t) of the same chains over the same lags. Flatness: the slope ln(G_2/G_1)/ln(t_2/t_1) between the "
              "window's two halves (G_k their mean G, t_k the geometric mean of their lags; error from the halves' errors, "
              "an upper bound): a plateau has 0. Network: xi kT/V, the modulus of the springs' phantom network if they "
              "neither slid nor were renewed (xi = M - n_chains + 1, the cycle rank; docs/theory-slip-springs.md section 6).", "",
              "| Nb | window [ns] | G [MPa] | Rouse G [MPa] | excess | slope of G | Rouse's slope | network [MPa] |",
              "|---|---|---|---|---|---|---|---|"]
    for r in results:
        pl = summary["plateau"].get(str(r["chain_length"]))
        if pl is None:
            lines.append(f"| {r['chain_length']} | empty (tau_d/3 < 3 tau_e) | | | | | | |")
            continue
        slope = "G <= 0 in a half" if pl.get("slope") is None else f"{pl['slope'][0]:.2f} +- {pl['slope'][1]:.2f}"
        network = "" if pl.get("network") is None else f"{pl['network'][0]:.3g} +- {pl['network'][1]:.1g}"
        lines.append(f"| {r['chain_length']} | {pl['from_ns']:.3g}-{pl['to_ns']:.3g} | {pl['G'][0]:.3g} +- {pl['G'][1]:.2g} | "
                     f"{pl['G_rouse']:.3g} | {pl['G'][0] - pl['G_rouse']:.3g} | {slope} | {pl['rouse_slope']:.2f} | {network} |")
    lines += ["", "## Against experiment (polyethylene melt)", "",
              "| quantity | this model | experiment | source | |", "|---|---|---|---|---|"]
    pl = summary["plateau"].get(str(results[-1]["chain_length"]))
    exp = EXPERIMENT
    if pl is not None:
        lines.append(f"| G_N^0 [MPa] (longest chain's plateau) | {pl['G'][0]:.3g} +- {pl['G'][1]:.2g} | {exp['G_N0_MPa'][0]} | "
                     f"{exp['G_N0_MPa'][1]} | {exp['G_N0_MPa'][2]} |")
        me = summary["M_e_from_plateau"]
        lines.append(f"| M_e [g/mol] from G_N^0 = 4 rho RT/(5 M_e) | {me[0]:.3g} +- {me[1]:.2g} (input: {scene.slip_springs.entanglement_mass:.0f}) "
                     f"| {exp['M_e'][0]:.0f} | {exp['M_e'][1]} | {exp['M_e'][2]} |")
    for name, keys in (("D_cm", ("D_exponent", "D_exponent_pearson")), ("eta_0", ("eta_exponent", "eta_exponent_pearson"))):
        fit = summary.get(f"{name}_exponent_longest3") or summary.get(f"{name}_exponent_all")
        for key in keys:
            lines.append(f"| {name} ~ M^a, a | {fit[0]:.2f} +- {fit[1]:.2f} | {exp[key][0]} | {exp[key][1]} | {exp[key][2]} |"
                         if fit else f"| {name} exponent | - | {exp[key][0]} | {exp[key][1]} | {exp[key][2]} |")
    lines += ["", "The authors' own slip-spring results for polyethylene (Sgouros, Megariotis and Theodorou, Macromolecules 50, "
              "4524, 2017) are not in this repository and were not found by its literature search: not compared. "
              "Absolute D and eta_0 are not compared either: they scale with the scene's monomer friction, which the paper "
              "sets for its own purpose (Table 1), not from these measurements."]
    lines += ["", "`docs/rheology/entangled/without/` holds the same melt and time step without slip-springs "
              "(`--no-slip-springs`), `docs/rheology/entangled/minimum_image/` the runs made while springs were measured as "
              "the minimum image, each with its own results.md."]
    lines += ["", "![G(t), G', G''](gt.png)", "", "![g1 and its local slope](g1.png)", "", "![D, tau_d, eta_0 against M](d_of_m.png)", ""]
    path.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
