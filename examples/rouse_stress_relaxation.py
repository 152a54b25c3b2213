"""G(t) of an unentangled kernel-BD chain melt against the discrete Rouse form with the measured tau_p.

Table 1's HDPE at 450 K (Nm = 32 monomers per particle, Nc = 64), chains of
Nb particles joined by entropic springs of polyethylene's b (as
examples/chain_melt.py), NVT at the EoS density. One run, sampled on the fly:

- ``StressReporter`` feeds the pressure tensor (EoS, ideal, springs) to
  multiple-tau correlators, one per block; ``stress_relaxation`` gives G(t)
  with block errors, eta_0 and G', G'';
- the Rouse amplitudes X_p (p = 1 .. Nb-1) of every chain feed another
  multiple-tau correlator; tau_p is fitted to ln C_p = -t/tau_p while
  C_p > exp(-2) (the fit of ``analysis.polymers``), with jackknife errors over chains;
- the Rouse form ``G_R(t) = (n_chains kT/V) sum_p exp(-2 t/tau_p)`` (Doi &
  Edwards 1986, eq. 4.158, discrete modes) is compared with G(t) past the
  fast non-bonded decay: the lags where the unbonded fluid's G(t), from a
  shorter run of the same particles without springs, has fallen below its
  own error.

Writes results.md, results.json and g_of_t.png to --out.

    NUMBA_NUM_THREADS=1 python examples/rouse_stress_relaxation.py --tau1 80 --fluid-tau1 16 --out docs/rheology
    python examples/rouse_stress_relaxation.py --quick --out /tmp/rheology    # a smoke run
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
from openmm_kernelbd import BrownianDynamics, KernelBDModel, StressReporter, critical_timestep, stress_relaxation  # noqa: E402
from openmm_kernelbd.analysis import Estimate  # noqa: E402
from openmm_kernelbd.analysis import rouse  # noqa: E402
from openmm_kernelbd.analysis.correlator import MultipleTauCorrelator  # noqa: E402
from openmm_kernelbd.chains import polyethylene_r2_per_mass, strand_bond_length  # noqa: E402
from openmm_kernelbd.provenance import describe_machine  # noqa: E402
from openmm_kernelbd.scenes import hdpe_melt  # noqa: E402

#: ln C_p = -t/tau is fitted while C_p > exp(-FIT_DECAY), as analysis.polymers does.
FIT_DECAY = 2.0
#: Blocks of the G(t) errors.
BLOCKS = 10
#: A lag is "past the fast decay" once the unbonded fluid's |G| is below this many of its errors.
FAST_DECAY_SIGMAS = 2.0
#: ... and stays there for this many consecutive lags (a factor ~1.5 in time at p = 16, m = 2).
FAST_DECAY_LAGS = 5
#: Lags compared with the Rouse form: where G_R is above this many errors of G (else only noise is compared).
SIGNAL_SIGMAS = 3.0


def parse(argv=None):
    parser = script_parser(__doc__, out="docs/rheology", quick="a smoke run of seconds")
    parser.add_argument("--chains", type=int, default=50)
    parser.add_argument("--chain-length", type=int, default=10)
    parser.add_argument("--nc", type=float, default=64.0)
    parser.add_argument("--dt-fraction", type=float, default=0.1, help="time step / dt_crit (kernel and springs)")
    parser.add_argument("--tau1", type=float, default=200.0, help="production run in Rouse times tau_1 (theory)")
    parser.add_argument("--fluid-tau1", type=float, default=20.0, help="unbonded fluid run in tau_1")
    parser.add_argument("--equilibration-tau1", type=float, default=4.0)
    parser.add_argument("--sample", type=int, default=10, help="steps between stress and Rouse-mode samples")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    args.command = "python examples/rouse_stress_relaxation.py " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.quick:
        args.chains, args.chain_length, args.tau1, args.fluid_tau1, args.equilibration_tau1 = 20, 8, 1.5, 0.6, 0.2
    return args


class RouseModeReporter:
    """Feeds the Rouse amplitudes X_p (p = 1..Nb-1, every chain, x y z) to a multiple-tau correlator."""

    def __init__(self, interval, n_chains, chain_length):
        self.interval, self.n_chains, self.nb = interval, n_chains, chain_length
        p = np.arange(1, chain_length)
        self.weights = np.cos(np.outer(p, np.arange(1, chain_length + 1) - 0.5) * math.pi / chain_length) / chain_length
        self.correlator = MultipleTauCorrelator(n_chains * (chain_length - 1) * 3)

    def describeNextReport(self, simulation):
        return {"steps": self.interval - simulation.currentStep % self.interval, "periodic": False, "include": ["positions"]}

    def report(self, simulation, state):
        x = state.getPositions(asNumpy=True).value_in_unit(unit.nanometer).reshape(self.n_chains, self.nb, 3)
        self.correlator.add(np.einsum("pn,cnd->cpd", self.weights, x).ravel())


def fit_decay(t, c):
    end = int(np.argmax(c < math.exp(-FIT_DECAY))) if np.any(c < math.exp(-FIT_DECAY)) else len(c)
    if end < 3:
        raise ValueError("C_p fell below exp(-2) within 3 lags: sample more often")
    y = np.log(c[:end])
    return -float(np.dot(t[:end], t[:end]) / np.dot(t[:end], y))


def relaxation_times(reporter, sample_ps):
    """tau_p [ps] with jackknife errors over chains, from the mode correlator."""
    t = reporter.correlator.lags() * sample_ps
    per_chain = reporter.correlator.correlation().reshape(len(t), reporter.n_chains, reporter.nb - 1, 3).sum(axis=3)
    total = per_chain.sum(axis=1)
    out = []
    n = reporter.n_chains
    for m in range(reporter.nb - 1):
        tau = fit_decay(t, total[:, m] / total[0, m])
        loo = np.array([fit_decay(t, (total[:, m] - per_chain[:, k, m]) / (total[0, m] - per_chain[0, k, m])) for k in range(n)])
        out.append(Estimate(tau, math.sqrt((n - 1) / n * np.sum((loo - loo.mean()) ** 2))))
    return out


def run_stress(model, dynamics, n, steps, equilibration, args, chains):
    """Equilibrate, then sample stress (and Rouse modes with chains); returns the reporters and CPU seconds."""
    options = dict(chain_length=args.chain_length, bond_length=args.b) if chains else {}
    simulation = model.create_simulation(n, dynamics, seed=args.seed + (0 if chains else 1), platform="CPU",
                                         platform_properties={"Threads": "1"}, backend="numba", **options)
    simulation.step(equilibration)
    simulation.currentStep = 0
    stress = StressReporter(None, args.sample, block_samples=max(16, steps // args.sample // BLOCKS))
    simulation.reporters.append(stress)
    modes = None
    if chains:
        modes = RouseModeReporter(args.sample, args.chains, args.chain_length)
        simulation.reporters.append(modes)
    started, chunk = time.process_time(), max(args.sample, steps // 20 // args.sample * args.sample)
    done = 0
    while done < steps:
        simulation.step(min(chunk, steps - done))
        done = min(done + chunk, steps)
        if not args.no_progress:
            print(f"  {'melt' if chains else 'fluid'}: {done}/{steps} steps, {time.process_time() - started:.0f} s CPU", flush=True)
    return stress, modes, time.process_time() - started


def main(argv=None):
    args = parse(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    wall0, cpu0, load0 = time.perf_counter(), time.process_time(), os.getloadavg()
    scene = hdpe_melt(32, 1.0)
    fluid, nb = scene.fluid, args.chain_length
    n = args.chains * nb
    args.b = strand_bond_length(polyethylene_r2_per_mass(fluid.temperature), fluid.particle_mass)
    b = args.b.value_in_unit(unit.nanometer)
    model = KernelBDModel(fluid, n_neighbors=args.nc)
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    dynamics = BrownianDynamics(timestep=args.dt_fraction * critical_timestep(model, probe, bond_length=args.b), friction=scene.friction)
    kT, dt = fluid.kT, dynamics.dt
    tau1 = float(rouse.relaxation_time(1, nb, b, dynamics.zeta, kT))
    whole = args.sample * BLOCKS  # whole blocks of samples
    steps = int(round(args.tau1 * tau1 / dt / whole)) * whole
    fluid_steps = int(round(args.fluid_tau1 * tau1 / dt / whole)) * whole
    equilibration = int(round(args.equilibration_tau1 * tau1 / dt))
    box = model.box_length_for(n).value_in_unit(unit.nanometer)
    volume = float(box**3)
    print(f"N = {n}, b = {b:.4f} nm, dt = {dt:.4g} ps, theory tau_1 = {tau1 / 1000:.4g} ns, {steps} steps "
          f"(+{equilibration} equilibration), unbonded fluid {fluid_steps} steps", flush=True)

    stress, modes, cpu_melt = run_stress(model, dynamics, n, steps, equilibration, args, chains=True)
    fluid_stress, _, cpu_fluid = run_stress(model, dynamics, n, fluid_steps, equilibration, args, chains=False)
    sample_ps = args.sample * dt
    quantities = (sample_ps * unit.picosecond, volume * unit.nanometer**3, fluid.temperature)
    melt_g = stress_relaxation(stress.correlators, *quantities)
    fluid_g = stress_relaxation(fluid_stress.correlators, *quantities)
    tau = relaxation_times(modes, sample_ps)
    tau_values = np.array([t.value for t in tau])
    plateau = args.chains * kT / volume
    g_rouse = plateau * np.sum(np.exp(-2 * melt_g.times[:, None] / tau_values), axis=1)

    # past the fast decay: the first lag from which the fluid's G is within its noise for FAST_DECAY_LAGS lags
    # (a later single 2-sigma excursion is noise: 1 lag in 20 has one)
    n_common = min(len(fluid_g.times), len(melt_g.times))
    noisy = np.abs(fluid_g.G[:n_common]) < FAST_DECAY_SIGMAS * fluid_g.G_error[:n_common]
    runs = [i for i in range(n_common - FAST_DECAY_LAGS + 1) if noisy[i:i + FAST_DECAY_LAGS].all()]
    start = runs[0] if runs else len(melt_g.times)
    compare = np.zeros(len(melt_g.times), dtype=bool)
    compare[start:] = g_rouse[start:] > SIGNAL_SIGMAS * melt_g.G_error[start:]
    z = (melt_g.G - g_rouse) / melt_g.G_error
    chi2 = float(np.mean(z[compare] ** 2)) if compare.any() else float("nan")
    eta = melt_g.viscosity()
    eta_rouse = plateau * float(np.sum(tau_values)) / 2
    eta_fluid = fluid_g.viscosity()

    results = {
        "command": args.command, "machine": describe_machine(), "load_before": load0, "load_after": os.getloadavg(),
        "cpu_s": {"melt": cpu_melt, "fluid": cpu_fluid, "total": time.process_time() - cpu0},
        "wall_s": time.perf_counter() - wall0,
        "n_chains": args.chains, "chain_length": nb, "n_particles": n, "box_nm": box, "dt_ps": dt, "b_nm": b,
        "steps": steps, "fluid_steps": fluid_steps, "equilibration_steps": equilibration, "sample_steps": args.sample,
        "theory_tau_ps": [float(rouse.relaxation_time(p, nb, b, dynamics.zeta, kT)) for p in range(1, nb)],
        "tau_ps": [[t.value, t.error] for t in tau], "blocks": melt_g.n_blocks,
        "plateau_kj_mol_nm3": plateau, "fast_decay_end_ps": float(melt_g.times[start]) if start < len(melt_g.times) else None,
        "compared_lags": int(compare.sum()), "mean_z2": chi2,
        "max_abs_z": float(np.max(np.abs(z[compare]))) if compare.any() else None,
        "viscosity_kj_mol_nm3_ps": [eta.value, eta.error], "rouse_viscosity_kj_mol_nm3_ps": eta_rouse,
        "fluid_viscosity_kj_mol_nm3_ps": [eta_fluid.value, eta_fluid.error],
        "times_ps": melt_g.times.tolist(), "G": melt_g.G.tolist(), "G_error": melt_g.G_error.tolist(),
        "G_rouse": g_rouse.tolist(), "fluid_G": fluid_g.G.tolist(), "fluid_G_error": fluid_g.G_error.tolist(),
    }
    (args.out / "results.json").write_text(json.dumps(results, indent=1))
    write_markdown(args, results, melt_g, g_rouse, compare, tau)
    plot(args.out / "g_of_t.png", melt_g, fluid_g, g_rouse, compare, plateau)
    print((args.out / "results.md").read_text())
    return results


def write_markdown(args, r, melt_g, g_rouse, compare, tau):
    lines = [
        "# G(t) of an unentangled chain melt against the Rouse form",
        "",
        f"Command: `{r['command']}` (NUMBA_NUM_THREADS=1, OpenMM CPU platform, Threads 1, numba backend)  ",
        f"Machine: {r['machine']}; shared with other jobs, load average before {[round(x, 2) for x in r['load_before']]}, "
        f"after {[round(x, 2) for x in r['load_after']]}.  ",
        f"CPU time: melt {r['cpu_s']['melt'] / 60:.1f} min, unbonded fluid {r['cpu_s']['fluid'] / 60:.1f} min, "
        f"total {r['cpu_s']['total'] / 60:.1f} min (wall {r['wall_s'] / 60:.1f} min).",
        "",
        f"Table 1 HDPE (450 K, Nm = 32, Nc = {args.nc:g}), {r['n_chains']} chains of Nb = {r['chain_length']}, "
        f"b = {r['b_nm']:.4f} nm, NVT at the EoS density, box {r['box_nm']:.3f} nm, dt = {r['dt_ps']:.4g} ps = "
        f"{args.dt_fraction} dt_crit; {r['steps']} production steps ({args.tau1:g} theory tau_1) after "
        f"{r['equilibration_steps']} of equilibration; stress and Rouse modes sampled every {r['sample_steps']} steps into "
        f"multiple-tau correlators (p = 16, m = 2). G(t) errors: standard error over {r['blocks']} consecutive blocks.",
        "",
        "Measured Rouse times (fit of ln C_p = -t/tau_p while C_p > exp(-2); jackknife over chains):",
        "",
        "| p | tau_p theory [ns] | tau_p measured [ns] | measured/theory |",
        "|---|---|---|---|",
    ]
    for p, (theory, t) in enumerate(zip(r["theory_tau_ps"], tau), start=1):
        lines.append(f"| {p} | {theory / 1000:.4g} | {Estimate(t.value / 1000, t.error / 1000)} | {t.ratio_to(theory)} |")
    fast = r["fast_decay_end_ps"]
    lines += [
        "",
        f"Rouse form G_R(t) = (n_chains kT/V) sum_p exp(-2t/tau_p) with the measured tau_p; n_chains kT/V = "
        f"{r['plateau_kj_mol_nm3']:.5g} kJ/mol/nm^3 = {r['plateau_kj_mol_nm3'] * 1.6605390671738466e6 / 1e6:.4g} MPa.",
        f"The unbonded fluid's G(t) is within {FAST_DECAY_SIGMAS:g} errors of zero for {FAST_DECAY_LAGS} consecutive lags "
        f"from t = {fast / 1000 if fast is not None else float('nan'):.4g} ns: the fast non-bonded decay ends there.",
        f"Past it, at the {r['compared_lags']} lags where G_R exceeds {SIGNAL_SIGMAS:g} errors of G: "
        f"mean ((G - G_R)/err)^2 = {r['mean_z2']:.3g}, largest |G - G_R|/err = {r['max_abs_z'] if r['max_abs_z'] is None else round(r['max_abs_z'], 2)} "
        "(neighbouring lags are correlated, so the mean is not a chi^2 of independent points).",
        "",
        "| t [ns] | G [kJ/mol/nm^3] | G_R | G/G_R |",
        "|---|---|---|---|",
    ]
    for i in np.nonzero(compare)[0][:: max(1, int(compare.sum()) // 12)]:
        g = Estimate(melt_g.G[i], melt_g.G_error[i])
        lines.append(f"| {melt_g.times[i] / 1000:.4g} | {g} | {g_rouse[i]:.4g} | {g.ratio_to(g_rouse[i])} |")
    eta, eta_f = r["viscosity_kj_mol_nm3_ps"], r["fluid_viscosity_kj_mol_nm3_ps"]
    lines += [
        "",
        f"eta_0 = integral of G dt over the correlator's lags: melt {Estimate(*eta)} kJ/mol/nm^3 ps, unbonded fluid "
        f"{Estimate(*eta_f)}; the Rouse part alone, (n_chains kT/V) sum_p tau_p/2 = {r['rouse_viscosity_kj_mol_nm3_ps']:.4g} "
        "(1 kJ/mol/nm^3 ps = 1.6605e-6 Pa s).",
        "",
        "![G(t)](g_of_t.png)",
    ]
    (args.out / "results.md").write_text("\n".join(lines) + "\n")


def plot(path, melt_g, fluid_g, g_rouse, compare, plateau):
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    t = melt_g.times[1:] / 1000
    ax.errorbar(t, melt_g.G[1:] / plateau, melt_g.G_error[1:] / plateau, fmt="o", ms=3, label="chain melt G(t)")
    n = min(len(fluid_g.times), len(melt_g.times))
    ax.errorbar(fluid_g.times[1:n] / 1000, fluid_g.G[1:n] / plateau, fluid_g.G_error[1:n] / plateau, fmt="s", ms=2,
                alpha=0.5, label="unbonded fluid G(t)")
    ax.plot(t, g_rouse[1:] / plateau, "k-", label="Rouse, measured tau_p")
    if compare.any():
        ax.axvspan(melt_g.times[compare][0] / 1000, melt_g.times[compare][-1] / 1000, color="0.9", label="compared")
    ax.set_xscale("log")
    ax.set_yscale("symlog", linthresh=0.05)
    ax.set_xlabel("t [ns]")
    ax.set_ylabel("G(t) / (n_chains kT / V)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
