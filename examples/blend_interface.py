"""A symmetric A/B blend interface of kernel-particle chains: width and tension against Helfand-Tagami.

Table 1's HDPE melt (Helfand EoS, Nm = 32, kt_rm = 1, 450 K) as chains of Nb
particles joined by polyethylene's entropic springs (b from
``chains.polyethylene_r2_per_mass``), half of the chains labelled A and half
B, with the chi term ``E_chi = (chi kT/n_r) sum_{A-B} Cw w(r)`` (forces/chi.py).
The start is a random-walk melt whose chains are labelled by the z of their
centre of mass: the A chains fill one half of the periodic box, so there are
two flat A/B interfaces normal to z; the total density is held by the EoS
(NVT at the EoS reference density). For each chi it measures

- the A composition profile phi_A(z) = n_A/(n_A + n_B) (histogram, re-centred
  every frame on the A slab's circular mean), fitted with
  ``phi_A = 1/2 [tanh(2 (z + h)/w) - tanh(2 (z - h)/w)]``: w is the
  Helfand-Tagami width (1 / the largest slope of phi);
- the tension from the pressure-tensor anisotropy,
  ``gamma = (Lz/2) (P_zz - (P_xx + P_yy)/2)`` (two interfaces), the tensor
  being the ideal + EoS pair virial (``pressure.virial_pressure``), the chi
  virial (``forces.chi.chi_virial``) and the springs' virial ``-k sum d (x) d / V``;
- the effective chi of the kernel model, ``chi_eff = chi Cw <sum_{j != k} w(r_jk)>/n_r``:
  the chi energy per A particle in a uniformly mixed melt is
  chi_eff kT phi_B, which is chi kT phi_B only when the kernel density of the
  others equals n_r.

Theory (docs/blend/README.md): Helfand-Tagami for N -> infinity,
``w = 2 b/sqrt(6 chi)``, ``gamma = b n kT sqrt(chi/6)``; the finite-chain
corrections of Broseta, Fredrickson, Helfand and Leibler (Macromolecules 23,
132 (1990)) for a symmetric blend, ``w = w_inf (1 - 4 ln2/(chi N))^(-1/2)`` and
``gamma = gamma_inf (1 - pi^2/(6 chi N))``; and the kernel's own range: the
chi energy couples an A particle with the B density smoothed over rc, which
in a gradient expansion adds ``chi <r^2>_w/6 |grad phi|^2`` (``<r^2>_w =
rc^2/4`` for Lucy's kernel) to the chains' ``b^2/(24 phi(1 - phi)) |grad phi|^2``,
so ``w = (2/sqrt(6 chi)) sqrt(b^2 + chi <r^2>_w)`` and the tension follows by
quadrature (``kernel_square_gradient_theory``).

    nice -n 19 python examples/blend_interface.py --no-progress --out docs/blend   # committed results
    python examples/blend_interface.py --quick --out /tmp/blend                    # smoke run (seconds)
"""

from __future__ import annotations

import csv
import math
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import openmm.unit as unit  # noqa: E402
from scipy.integrate import quad  # noqa: E402
from scipy.optimize import curve_fit  # noqa: E402

from openmm_kernelbd import BrownianDynamics, KernelBDModel, units  # noqa: E402
from openmm_kernelbd.analysis import block_average  # noqa: E402
from openmm_kernelbd.chains import polyethylene_r2_per_mass, random_walk_positions, spring_constant, strand_bond_length  # noqa: E402
from openmm_kernelbd.density import kernel_densities  # noqa: E402
from openmm_kernelbd.forces.chi import chi_virial  # noqa: E402
from openmm_kernelbd.stability.guard import StabilityGuard  # noqa: E402
from openmm_kernelbd.pressure import virial_pressure  # noqa: E402
from openmm_kernelbd.provenance import describe_machine  # noqa: E402
from openmm_kernelbd.running.runner import run  # noqa: E402
from openmm_kernelbd.scenes import hdpe_melt  # noqa: E402
from openmm_kernelbd.stability import critical_timestep  # noqa: E402
from openmm_kernelbd.scripting import script_parser, write_csv  # noqa: E402

#: kJ/mol/nm^2 -> mN/m: 1e3 J / N_A per 1e-18 m^2, times 1e3 mN/N.
MN_PER_M = 1e3 / 6.02214076e23 / 1e-18 * 1e3

FULL = dict(nc=32, chain_length=10, lateral_rc=4.0, box_z_rc=12.0, chis=(0.5, 1.0, 2.0, 4.0), dt_fraction=0.3,
            equilibration_rouse=2.5, production_rouse=6.0, sample_steps=40, bin_nm=0.25)
QUICK = dict(nc=32, chain_length=5, lateral_rc=2.2, box_z_rc=5.0, chis=(1.0, 4.0), dt_fraction=0.3,
             equilibration_rouse=0.5, production_rouse=1.0, sample_steps=10, bin_nm=0.5)


# -- theory ---------------------------------------------------------------------------------


def helfand_tagami(b: float, n: float, kT: float, chi: float) -> tuple[float, float]:
    """N -> infinity: width 2b/sqrt(6 chi) [nm] and tension b n kT sqrt(chi/6) [kJ/mol/nm^2]."""
    return 2.0 * b / math.sqrt(6.0 * chi), b * n * kT * math.sqrt(chi / 6.0)


def finite_chain_factors(chi_n: float) -> tuple[float, float]:
    """Broseta et al. (1990), symmetric blend of N-mers: w/w_inf and gamma/gamma_inf (chi N >> 1)."""
    width = (1.0 - 4.0 * math.log(2.0) / chi_n) ** -0.5 if chi_n > 4.0 * math.log(2.0) else math.nan
    return width, 1.0 - math.pi**2 / (6.0 * chi_n)


def kernel_square_gradient_theory(b: float, n: float, kT: float, chi: float, r2_kernel: float) -> tuple[float, float]:
    """Width [nm] and tension [kJ/mol/nm^2] with the kernel's gradient term (module docstring), N -> infinity.

    ``f = chi phi (1 - phi)``, ``kappa(phi) = b^2/(24 phi (1 - phi)) + chi <r^2>_w/6``
    (per particle, times n kT): ``w = 1/phi'(0) = sqrt(kappa(1/2)/f(1/2))``,
    ``gamma = 2 n kT int_0^1 sqrt(kappa f) dphi``.
    """
    def kappa(phi):
        return b**2 / (24.0 * phi * (1.0 - phi)) + chi * r2_kernel / 6.0

    width = math.sqrt(kappa(0.5) / (0.25 * chi))
    gamma = 2.0 * n * kT * quad(lambda p: math.sqrt(kappa(p) * chi * p * (1.0 - p)), 0.0, 1.0, limit=200)[0]
    return width, gamma


# -- set-up and measurement ---------------------------------------------------------------------


def slab_start(model, settings, b, seed):
    """Random-walk chains in the box, the half with the lower centre-of-mass z labelled A.

    Returns positions [nm] (chains whole, centres of mass inside the box), the box
    [nm] and the species per chain.
    """
    nb = settings["chain_length"]
    lateral = settings["lateral_rc"] * model.rc
    box = np.array([lateral, lateral, settings["box_z_rc"] * model.rc])
    n_chains = int(round(model.fluid.reference_number_density * np.prod(box) / nb / 2)) * 2  # even: A and B halves
    positions = random_walk_positions(n_chains * nb, nb, box, b, seed=seed).reshape(n_chains, nb, 3)
    centres = positions.mean(axis=1)
    positions -= (box * np.floor(centres / box))[:, None, :]  # whole chains, centres in the box
    order = np.argsort(positions.mean(axis=1)[:, 2])
    species = np.ones(n_chains, dtype=int)
    species[order[: n_chains // 2]] = 0
    return positions.reshape(-1, 3), box, species


def pressure_tensor(model, species, positions, box, chain_length, b):
    """Ideal + EoS + chi + springs [kJ/mol/nm^3], (3, 3); positions unwrapped [nm] (chains whole)."""
    tensor = virial_pressure(model, positions, box) + chi_virial(model, species, positions, box)
    bonds = (positions.reshape(-1, chain_length, 3)[:, :-1] - positions.reshape(-1, chain_length, 3)[:, 1:]).reshape(-1, 3)
    k = spring_constant(b, model.fluid.kT)
    return tensor - k * np.einsum("pa,pb->ab", bonds, bonds) / float(np.prod(box))


def centred_z(z, centre_of, length):
    """z relative to the circular mean of ``centre_of`` (the A particles' z), in [-L/2, L/2)."""
    angle = 2.0 * math.pi * centre_of / length
    centre = length / (2.0 * math.pi) * math.atan2(np.mean(np.sin(angle)), np.mean(np.cos(angle)))
    return (z - centre + 0.5 * length) % length - 0.5 * length


def slab_profile(z, h, w):
    return 0.5 * (np.tanh(2.0 * (z + h) / w) - np.tanh(2.0 * (z - h) / w))


def run_blend(scene, settings, chi, b, seed, progress):
    model = KernelBDModel(scene.fluid, n_neighbors=settings["nc"], chi=chi)
    nb = settings["chain_length"]
    probe = BrownianDynamics(timestep=1 * unit.picosecond, friction=scene.friction)
    estimate = critical_timestep(model, probe, bond_length=b * unit.nanometer).value_in_unit(unit.picosecond)
    dt = settings["dt_fraction"] * estimate
    dynamics = BrownianDynamics(timestep=dt * unit.picosecond, friction=scene.friction)
    positions, box, chain_species = slab_start(model, settings, b, seed)
    species = np.repeat(chain_species, nb)
    simulation = model.create_simulation(len(positions), dynamics, box_length=box * unit.nanometer, positions=positions * unit.nanometer, seed=seed,
                                         chain_length=nb, bond_length=b * unit.nanometer, species=chain_species,
                                         platform="CPU", platform_properties={"Threads": "1"})
    kT = scene.fluid.kT
    tau_rouse = dynamics.zeta * b**2 * nb**2 / (3.0 * math.pi**2 * kT)  # ps, longest Rouse time
    every = settings["sample_steps"]
    guard = StabilityGuard(model, dynamics, interval=10 * every, bond_length=b * unit.nanometer)
    run(simulation, int(settings["equilibration_rouse"] * tau_rouse / dt), guard, progress=progress, description=f"equilibrate chi={chi:g}")
    edges = np.arange(-0.5 * box[2], 0.5 * box[2] + 1e-9, settings["bin_nm"])
    counts_a, counts_b = np.zeros(len(edges) - 1), np.zeros(len(edges) - 1)
    gammas, pzz, others = [], [], []
    n_samples = max(int(settings["production_rouse"] * tau_rouse / dt / every), 16)
    self_value = model.kernel.self_value(model.rc)
    started = time.perf_counter()
    for _ in range(n_samples):
        run(simulation, every, guard, progress=False)
        x = simulation.context.getState(getPositions=True).getPositions(asNumpy=True).value_in_unit(unit.nanometer)
        z = centred_z(x[:, 2], x[species == 0, 2], box[2])
        counts_a += np.histogram(z[species == 0], edges)[0]
        counts_b += np.histogram(z[species == 1], edges)[0]
        tensor = pressure_tensor(model, species, x, box, nb, b)
        gammas.append(0.5 * box[2] * (tensor[2, 2] - 0.5 * (tensor[0, 0] + tensor[1, 1])))
        pzz.append(tensor[2, 2])
        others.append(np.mean(kernel_densities(x, box, model.kernel, model.rc, model.cw)) - model.cw * self_value)
    wall = time.perf_counter() - started
    centres = 0.5 * (edges[1:] + edges[:-1])
    total = counts_a + counts_b
    phi = np.divide(counts_a, total, out=np.full_like(counts_a, np.nan), where=total > 0)
    good = total > 0
    (h, w), cov = curve_fit(slab_profile, centres[good], phi[good], p0=[0.25 * box[2], 2.0])
    density = total / (n_samples * box[0] * box[1] * settings["bin_nm"])
    return {
        "model": model, "dt": dt, "estimate": estimate, "tau_rouse": tau_rouse, "n_particles": len(x), "box": box,
        "steps": simulation.currentStep, "centres": centres, "phi": phi, "density": density,
        "width": abs(w), "width_err": math.sqrt(cov[1, 1]), "half": h,
        "gamma": block_average(np.array(gammas), n_blocks=8), "p_zz": block_average(np.array(pzz), n_blocks=8),
        "chi_eff": chi * model.cw * float(np.mean(others)) / scene.fluid.reference_number_density,
        "n_mean": len(x) / float(np.prod(box)), "wall_s": wall,
    }


def _bar(pressure: float) -> float:
    return units.as_pressure(pressure).value_in_unit(unit.bar)


# -- main -----------------------------------------------------------------------------------------


def parse(argv):
    parser = script_parser(__doc__, out="docs/blend", quick="a small box and short runs (seconds)")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--chis", type=float, nargs="+", help="chi values (default 0.5 1 2 4)")
    parser.add_argument("--kt-rm", type=float, default=1.0, help="the melt's reduced compressibility (Table 1's kt_rm); 1 is Table 1's")
    parser.add_argument("--equilibration-rouse", type=float, help="equilibration in Rouse times (default: the run's setting)")
    parser.add_argument("--lateral-rc", type=float, help="the box's x and y edges in kernel ranges (default: the run's setting)")
    return parser.parse_args(argv)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    args = parse(argv)
    settings = dict(QUICK if args.quick else FULL)
    if args.chis:
        settings["chis"] = tuple(args.chis)
    for key in ("equilibration_rouse", "lateral_rc"):
        if getattr(args, key) is not None:
            settings[key] = getattr(args, key)
    args.out.mkdir(parents=True, exist_ok=True)
    scene = hdpe_melt(32, args.kt_rm)
    b = strand_bond_length(polyethylene_r2_per_mass(scene.fluid.temperature), scene.fluid.mass * unit.dalton).value_in_unit(unit.nanometer)
    kT, nb = scene.fluid.kT, settings["chain_length"]
    started = time.perf_counter()
    rows, runs = [], []
    for chi in settings["chis"]:
        result = run_blend(scene, settings, chi, b, args.seed, not args.no_progress)
        runs.append(result)
        model = result["model"]
        n = result["n_mean"]
        r2_kernel = 0.25 * model.rc**2  # <r^2> of Lucy's kernel
        row = {"chi": chi, "chi_N": chi * nb, "chi_eff": result["chi_eff"], "N_particles": result["n_particles"],
               "dt_ps": result["dt"], "steps": result["steps"], "rouse_times": result["steps"] * result["dt"] / result["tau_rouse"],
               "width_nm": result["width"], "width_err_nm": result["width_err"],
               "gamma_mN_m": result["gamma"].value * MN_PER_M, "gamma_err_mN_m": result["gamma"].error * MN_PER_M,
               "p_zz_bar": _bar(result["p_zz"].value), "p_zz_err_bar": _bar(result["p_zz"].error)}
        for label, x in (("", chi), ("_eff", result["chi_eff"])):
            w_inf, g_inf = helfand_tagami(b, n, kT, x)
            fw, fg = finite_chain_factors(x * nb)
            w_k, g_k = kernel_square_gradient_theory(b, n, kT, x, r2_kernel)
            row |= {f"ht_width{label}_nm": w_inf, f"ht_gamma{label}_mN_m": g_inf * MN_PER_M,
                    f"ht_finite_width{label}_nm": w_inf * fw, f"ht_finite_gamma{label}_mN_m": g_inf * fg * MN_PER_M,
                    f"kernel_width{label}_nm": w_k, f"kernel_gamma{label}_mN_m": g_k * MN_PER_M,
                    f"kernel_finite_width{label}_nm": w_k * fw, f"kernel_finite_gamma{label}_mN_m": g_k * fg * MN_PER_M}
        row["production_wall_s"] = result["wall_s"]
        rows.append(row)
    write_csv(args.out / "blend.csv", rows)
    with open(args.out / "profiles.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["z_nm"] + [f"phi_A_chi{r['chi']:g}" for r in rows] + [f"n_chi{r['chi']:g}_nm3" for r in rows])
        for k, z in enumerate(runs[0]["centres"]):
            writer.writerow([f"{z:.4f}"] + [f"{r['phi'][k]:.5g}" for r in runs] + [f"{r['density'][k]:.5g}" for r in runs])

    figure, axes = plt.subplots(1, 3, figsize=(15, 4))
    for row, result in zip(rows, runs):
        line = axes[0].plot(result["centres"], result["phi"], ".", ms=3, label=f"chi = {row['chi']:g}")[0]
        axes[0].plot(result["centres"], slab_profile(result["centres"], result["half"], result["width"]), "-", lw=0.8, color=line.get_color())
    axes[0].set_xlabel("z - z_A [nm]")
    axes[0].set_ylabel("phi_A")
    axes[0].set_title("composition: points, tanh fit")
    axes[0].legend(fontsize=8)
    chis = np.array([r["chi"] for r in rows])
    grid = np.geomspace(chis.min() * 0.8, chis.max() * 1.2, 50)
    n = runs[0]["n_mean"]
    r2_kernel = 0.25 * runs[0]["model"].rc ** 2
    axes[1].errorbar(chis, [r["width_nm"] for r in rows], yerr=[r["width_err_nm"] for r in rows], fmt="o", label="simulation")
    axes[1].plot(grid, [helfand_tagami(b, n, kT, c)[0] for c in grid], "-", label="Helfand-Tagami")
    axes[1].plot(grid, [helfand_tagami(b, n, kT, c)[0] * finite_chain_factors(c * nb)[0] for c in grid], "--", label="HT, finite N")
    axes[1].plot(grid, [kernel_square_gradient_theory(b, n, kT, c, r2_kernel)[0] * finite_chain_factors(c * nb)[0] for c in grid], ":", label="HT + kernel range, finite N")
    axes[1].set_xscale("log")
    axes[1].set_xlabel("chi")
    axes[1].set_ylabel("width w [nm]")
    axes[1].legend(fontsize=8)
    axes[2].errorbar(chis, [r["gamma_mN_m"] for r in rows], yerr=[r["gamma_err_mN_m"] for r in rows], fmt="o", label="simulation")
    axes[2].plot(grid, [helfand_tagami(b, n, kT, c)[1] * MN_PER_M for c in grid], "-", label="Helfand-Tagami")
    axes[2].plot(grid, [helfand_tagami(b, n, kT, c)[1] * finite_chain_factors(c * nb)[1] * MN_PER_M for c in grid], "--", label="HT, finite N")
    axes[2].plot(grid, [kernel_square_gradient_theory(b, n, kT, c, r2_kernel)[1] * finite_chain_factors(c * nb)[1] * MN_PER_M for c in grid], ":", label="HT + kernel range, finite N")
    axes[2].set_xscale("log")
    axes[2].set_xlabel("chi")
    axes[2].set_ylabel("gamma [mN/m]")
    axes[2].legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(args.out / "blend.png", dpi=120)
    plt.close(figure)

    first = runs[0]
    lines = [
        "# A/B blend interface of kernel-particle chains: width and tension against Helfand-Tagami",
        "",
        f"Made by `python examples/blend_interface.py {' '.join(argv)}` ({time.perf_counter() - started:.0f} s, 1 thread) on {describe_machine()}.",
        "",
        f"HDPE (Table 1, Nm = 32, kt_rm = {args.kt_rm:g}, 450 K), Nc = {settings['nc']} (rc = {first['model'].rc:.3f} nm), Cw = 1, chains of Nb = {nb} "
        f"particles, b = {b:.3f} nm, box {first['box'][0]:.2f} x {first['box'][1]:.2f} x {first['box'][2]:.2f} nm, "
        f"n = {first['n_mean']:.4f} nm^-3, NVT Euler at {settings['dt_fraction']} x the estimated critical step (kernel + chi + springs). "
        f"Longest Rouse time tau_R = {first['tau_rouse'] / 1e3:.1f} ns; equilibration {settings['equilibration_rouse']} tau_R, "
        f"production {settings['production_rouse']} tau_R, a sample every {settings['sample_steps']} steps, errors from 8 blocks.",
        "",
        "Width w (tanh fit, 1/max slope of phi_A) and tension gamma against Helfand-Tagami (HT, N -> infinity), HT with the "
        "finite-N factors of Broseta et al. (1990), and HT with the kernel's gradient term and the finite-N factors, "
        "each evaluated at the bare chi and at the kernel model's chi_eff:",
        "",
        "| chi | chi N | chi_eff | N | dt [ps] | steps | tau_R run | w sim [nm] | w HT | w HT finite N | w HT+kernel finite N | w (chi_eff): HT / HT+kernel finite N | gamma sim [mN/m] | gamma HT | gamma HT finite N | gamma HT+kernel finite N | gamma (chi_eff): HT / HT+kernel finite N | P_zz [bar] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['chi']:g} | {r['chi_N']:g} | {r['chi_eff']:.3f} | {r['N_particles']} | {r['dt_ps']:.3g} | {r['steps']} | {r['rouse_times']:.1f} | "
            f"{r['width_nm']:.3f} ± {r['width_err_nm']:.3f} | {r['ht_width_nm']:.3f} | {r['ht_finite_width_nm']:.3f} | {r['kernel_finite_width_nm']:.3f} | "
            f"{r['ht_width_eff_nm']:.3f} / {r['kernel_finite_width_eff_nm']:.3f} | "
            f"{r['gamma_mN_m']:.3f} ± {r['gamma_err_mN_m']:.3f} | {r['ht_gamma_mN_m']:.3f} | {r['ht_finite_gamma_mN_m']:.3f} | {r['kernel_finite_gamma_mN_m']:.3f} | "
            f"{r['ht_gamma_eff_mN_m']:.3f} / {r['kernel_finite_gamma_eff_mN_m']:.3f} | {r['p_zz_bar']:.2f} ± {r['p_zz_err_bar']:.2f} |"
        )
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return rows


if __name__ == "__main__":
    main()
